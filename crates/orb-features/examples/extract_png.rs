//! `orb-features` alone on a picture of your own: ORB-SLAM2's extraction (2000 features, 8
//! levels, scale 1.2) on a PNG, the keypoints per pyramid level printed and, with a second path,
//! drawn onto a copy of the image (a cross per keypoint, coloured by its level: red for the
//! finest, then orange, yellow, green, cyan, blue, violet, pink).
//!
//! ```sh
//! cargo run --release -p orb-features --example extract_png -- IMAGE.png [KEYPOINTS.png]
//! ```
//!
//! Colour images are converted to 8-bit grey first, as ORB-SLAM2 does.

#![allow(clippy::print_stdout)] // an example prints what it does

use std::error::Error;
use std::path::Path;

use orb_features::{Features, ImageView, OrbExtractor, OrbParams};

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args_os().skip(1);
    let (Some(input), output) = (args.next(), args.next()) else {
        return Err("usage: extract_png IMAGE.png [KEYPOINTS.png]".into());
    };
    let input = Path::new(&input);
    let grey = image::open(input).map_err(|e| format!("{}: {e}", input.display()))?.into_luma8();
    let (width, height) = (grey.width() as usize, grey.height() as usize);

    let params = OrbParams::default();
    let mut extractor = OrbExtractor::new(params)?;
    let mut features = Features::default();
    extractor
        .extract(ImageView::packed(grey.as_raw(), width, height)?, &mut features)
        .map_err(|e| format!("{}: {e}", input.display()))?;

    println!("{}: {width} × {height}, {} keypoints", input.display(), features.keypoints.len());
    for level in 0..params.n_levels {
        let count = features.keypoints.iter().filter(|k| usize::from(k.octave) == level).count();
        println!("  level {level} (scale {:.3}): {count}", extractor.scales()[level]);
    }

    if let Some(output) = output {
        let output = Path::new(&output);
        // A cross of 3-pixel arms per keypoint, coloured by its pyramid level.
        const LEVEL_COLOURS: [[u8; 3]; 8] = [
            [255, 64, 64],
            [255, 160, 0],
            [240, 240, 0],
            [64, 220, 64],
            [0, 200, 255],
            [64, 96, 255],
            [200, 64, 255],
            [255, 64, 200],
        ];
        let mut drawn = image::DynamicImage::ImageLuma8(grey).into_rgb8();
        for k in &features.keypoints {
            let (x, y) = (k.x.round() as i64, k.y.round() as i64);
            let colour = image::Rgb(LEVEL_COLOURS[usize::from(k.octave) % LEVEL_COLOURS.len()]);
            for d in -3..=3 {
                for (px, py) in [(x + d, y), (x, y + d)] {
                    if (0..width as i64).contains(&px) && (0..height as i64).contains(&py) {
                        drawn.put_pixel(px as u32, py as u32, colour);
                    }
                }
            }
        }
        // Written beside the target and renamed, so a failed run leaves no half-written file.
        let partial = output.with_extension("partial.png");
        drawn.save(&partial).map_err(|e| format!("{}: {e}", partial.display()))?;
        std::fs::rename(&partial, output).map_err(|e| format!("{}: {e}", output.display()))?;
        println!("keypoints drawn in {}", output.display());
    }
    Ok(())
}
