//! `slam extract`: ORB features of images, one text file per image.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use slam::dataset_io::{self, Settings};
use slam::orb_features::{Features, ImageView, OrbExtractor, OrbParams};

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

pub(crate) fn run(args: &ExtractArgs) -> Result<()> {
    let params = params(args)?;
    let mut extractor = OrbExtractor::new(params)?;
    let mut features = Features::default();
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut times_ms = Vec::with_capacity(args.images.len());
    for path in &args.images {
        let image = dataset_io::load_gray(path, None)?;
        let view = ImageView::packed(image.as_raw(), image.width() as usize, image.height() as usize)?;
        let start = Instant::now();
        extractor.extract(view, &mut features).with_context(|| format!("{}", path.display()))?;
        times_ms.push(start.elapsed().as_secs_f64() * 1e3);
        let Some(stem) = path.file_stem() else { bail!("{}: not a file name", path.display()) };
        let out = args.out.join(format!("{}.txt", stem.to_string_lossy()));
        dataset_io::write_atomically(&out, features_text(&features).as_bytes())?;
        println!("{}: {} keypoints -> {}", path.display(), features.keypoints.len(), out.display());
    }
    times_ms.sort_by(f64::total_cmp);
    let median = times_ms[times_ms.len() / 2];
    println!(
        "{} images, median {median:.2} ms per image (single thread, {} features, {} levels)",
        times_ms.len(),
        params.n_features,
        params.n_levels
    );
    Ok(())
}
