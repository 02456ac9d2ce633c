//! Map files on disk: [`save_map`] writes a run's map atomically (temporary file, then rename),
//! [`load_map`] reads one back and checks that it fits the run that loads it — the same
//! vocabulary (by fingerprint: the file names it, it does not copy it), the same camera, image
//! size and pyramid. The format itself is `map::file`'s.

use std::path::{Path, PathBuf};

use loop_closing::Vocabulary;
use map::{Map, MapFileError, MapFileInfo};

use crate::system::SequenceSetup;

/// Why a map file could not be written or used.
#[derive(Debug, thiserror::Error)]
pub enum MapFileProblem {
    /// Writing failed (the error names the file).
    #[error(transparent)]
    Write(#[from] dataset_io::Error),
    /// Reading failed.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        error: std::io::Error,
    },
    /// Not a valid map file.
    #[error("{path}: {error}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        error: MapFileError,
    },
    /// A valid map that this run cannot use.
    #[error("{path}: {problem}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// How it differs from the run.
        problem: String,
    },
}

/// What `setup` and `vocabulary` would write into a map file.
pub fn map_info(setup: &SequenceSetup, vocabulary: Option<&Vocabulary>) -> MapFileInfo {
    let rig = setup.camera.rig;
    let c = rig.camera;
    MapFileInfo {
        vocabulary: vocabulary.map(Vocabulary::fingerprint),
        camera: [c.fx, c.fy, c.cx, c.cy, rig.bf()],
        image_size: (setup.camera.size.0 as u32, setup.camera.size.1 as u32),
        pyramid: (setup.orb.n_levels as u32, setup.orb.scale_factor),
    }
}

/// Writes `map` to `path` atomically, described by [`map_info`].
pub fn save_map(
    path: &Path,
    map: &Map,
    setup: &SequenceSetup,
    vocabulary: Option<&Vocabulary>,
) -> Result<(), MapFileProblem> {
    let bytes = map.to_file_bytes(&map_info(setup, vocabulary));
    Ok(dataset_io::write_atomically(path, &bytes)?)
}

/// Reads the map file at `path` and checks it was made with this `setup` and `vocabulary`.
pub fn load_map(
    path: &Path,
    setup: &SequenceSetup,
    vocabulary: Option<&Vocabulary>,
) -> Result<Map, MapFileProblem> {
    let bytes =
        std::fs::read(path).map_err(|error| MapFileProblem::Io { path: path.to_path_buf(), error })?;
    let (map, info) = Map::from_file_bytes(&bytes)
        .map_err(|error| MapFileProblem::Format { path: path.to_path_buf(), error })?;
    let ours = map_info(setup, vocabulary);
    let mismatch = |problem: String| Err(MapFileProblem::Mismatch { path: path.to_path_buf(), problem });
    match (info.vocabulary, ours.vocabulary) {
        (Some(theirs), Some(mine)) if theirs != mine => {
            return mismatch(format!(
                "made with another vocabulary (fingerprint {theirs:016x}; this run's is {mine:016x})"
            ));
        }
        (Some(theirs), None) => {
            return mismatch(format!(
                "made with a vocabulary (fingerprint {theirs:016x}); this run has none, so it cannot relocalize in it"
            ));
        }
        _ => {}
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0);
    if !info.camera.iter().zip(&ours.camera).all(|(&a, &b)| close(a, b)) {
        return mismatch(format!(
            "made for another camera (fx fy cx cy bf = {:?}; this run's: {:?})",
            info.camera, ours.camera
        ));
    }
    if info.image_size != ours.image_size || info.pyramid != ours.pyramid {
        return mismatch(format!(
            "made for {}×{} images with {} levels × {} (this run: {}×{}, {} × {})",
            info.image_size.0,
            info.image_size.1,
            info.pyramid.0,
            info.pyramid.1,
            ours.image_size.0,
            ours.image_size.1,
            ours.pyramid.0,
            ours.pyramid.1
        ));
    }
    Ok(map)
}
