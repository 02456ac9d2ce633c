//! Where a run's vocabulary comes from: a file (ORB-SLAM2's `ORBvoc.txt` or this project's binary
//! form), or the built-in one that this project trains itself on frames of a synthetic street
//! and keeps in a cache folder.
//!
//! The built-in vocabulary is trained on [`BUILTIN_TRAINING_FRAMES`] left images of a world laid
//! out with seed [`BUILTIN_WORLD_SEED`] — not the built-in sequence's world (seed 1), so runs on
//! the built-in sequence recognize places with words learnt elsewhere. Rendering, extraction and
//! training are deterministic, so every machine builds the same file. The built-in vocabulary
//! needs the crate's `synth` feature (on by default).

use std::path::Path;

use loop_closing::{TrainParams, Vocabulary};
use orb_features::{Features, ImageView, OrbExtractor, OrbParams};
#[cfg(feature = "synth")]
use synth::{Scene, SynthConfig, builtin_trajectory};

use crate::system::SystemError;

/// World seed of the built-in vocabulary's training images.
pub const BUILTIN_WORLD_SEED: u64 = 2;
/// Training images of the built-in vocabulary: every [`BUILTIN_FRAME_STEP`]-th frame of the
/// built-in route through that world.
pub const BUILTIN_TRAINING_FRAMES: usize = 150;
/// Spacing of the training frames along the route.
pub const BUILTIN_FRAME_STEP: usize = 4;
/// Bumped whenever the recipe changes (the extractor, the training parameters or the synthetic
/// world's generator), so an old cached file is not taken for the new one.
#[cfg(feature = "synth")]
const BUILTIN_RECIPE: u32 = 2;

/// Tree shape of the built-in vocabulary: ORB-SLAM2's k = 10, L = 6.
pub fn builtin_params() -> TrainParams {
    TrainParams { k: 10, levels: 6, seed: 1, max_iterations: 100 }
}

/// Extracts ORB descriptors from `images` (on `threads` threads) and trains a vocabulary on them,
/// one training image per input image.
pub fn train_on_images(
    images: &[image::GrayImage],
    orb: OrbParams,
    params: TrainParams,
    threads: usize,
) -> Result<Vocabulary, SystemError> {
    let descriptors = extract_all(images, orb, threads)?;
    Ok(Vocabulary::train(&descriptors, params)?)
}

fn extract_all(
    images: &[image::GrayImage],
    orb: OrbParams,
    threads: usize,
) -> Result<Vec<Vec<[u8; 32]>>, SystemError> {
    let chunk = images.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|scope| {
        let workers: Vec<_> = images
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || -> Result<Vec<Vec<[u8; 32]>>, SystemError> {
                    let mut extractor = OrbExtractor::new(orb)?;
                    let mut features = Features::default();
                    part.iter()
                        .map(|img| {
                            let view =
                                ImageView::packed(img.as_raw(), img.width() as usize, img.height() as usize)
                                    .map_err(orb_features::ExtractError::from)?;
                            extractor.extract(view, &mut features)?;
                            Ok(features.descriptors.clone())
                        })
                        .collect()
                })
            })
            .collect();
        let mut all = Vec::with_capacity(images.len());
        for w in workers {
            all.extend(w.join().map_err(|_| SystemError::Thread("vocabulary extraction"))??);
        }
        Ok(all)
    })
}

/// The built-in vocabulary: read from `cache_dir` when an earlier run built it, else rendered,
/// trained and written there (atomically). Returns it with its file and whether it was built now.
/// `progress` is told how many training images are rendered.
#[cfg(feature = "synth")]
pub fn builtin(
    cache_dir: &Path,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Vocabulary, std::path::PathBuf, bool), SystemError> {
    let params = builtin_params();
    let path = cache_dir.join(format!(
        "vocabulary-builtin-r{BUILTIN_RECIPE}-k{}-L{}-seed{}.dfvoc",
        params.k, params.levels, BUILTIN_WORLD_SEED
    ));
    if path.is_file() {
        // A damaged cache file is rebuilt rather than fatal.
        if let Ok(v) = Vocabulary::load(&path) {
            return Ok((v, path, false));
        }
    }
    let images = builtin_training_images(threads, progress)?;
    let vocabulary = train_on_images(&images, OrbParams::default(), params, threads)?;
    std::fs::create_dir_all(cache_dir)
        .map_err(|e| SystemError::Config(format!("creating {}: {e}", cache_dir.display())))?;
    dataset_io::write_atomically(&path, &vocabulary.to_binary())?;
    Ok((vocabulary, path, true))
}

/// The left images the built-in vocabulary is trained on.
#[cfg(feature = "synth")]
pub fn builtin_training_images(
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<image::GrayImage>, SystemError> {
    let route = builtin_trajectory(BUILTIN_TRAINING_FRAMES * BUILTIN_FRAME_STEP);
    let mut config = SynthConfig::kitti_like(0, BUILTIN_WORLD_SEED);
    config.trajectory = route;
    let scene = Scene::new(config);
    let indices: Vec<usize> = (0..BUILTIN_TRAINING_FRAMES).map(|i| i * BUILTIN_FRAME_STEP).collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let chunk = indices.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|scope| {
        let workers: Vec<_> = indices
            .chunks(chunk)
            .map(|part| {
                let (scene, done) = (&scene, &done);
                scope.spawn(move || {
                    part.iter()
                        .map(|&i| {
                            let image = scene.render_frame(i, false).left;
                            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                            image
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        let mut images = Vec::with_capacity(indices.len());
        for w in workers {
            images.extend(w.join().map_err(|_| SystemError::Thread("vocabulary rendering"))?);
        }
        Ok(images)
    })
}

/// Writes a vocabulary atomically: ORB-SLAM2's text format when `path` ends in `.txt`, else the
/// binary form.
pub fn save(vocabulary: &Vocabulary, path: &Path) -> Result<(), SystemError> {
    let bytes = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("txt")) {
        vocabulary.to_text().into_bytes()
    } else {
        vocabulary.to_binary()
    };
    Ok(dataset_io::write_atomically(path, &bytes)?)
}
