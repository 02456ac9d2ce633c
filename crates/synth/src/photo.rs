//! Photo textures: patches cut from a folder of photographs (any street images; KITTI frames do)
//! tiled over facades, road and vegetation in place of the procedural textures.
//!
//! Each patch is mirrored into a tile twice its size, so that it tiles without seams (a seam
//! would be a line of false corners); mirroring keeps the patch's histogram, so the texture has
//! the photograph's own statistics, untouched. Road patches come from the bottom of the images
//! (the ground in front of a camera), facade patches from their upper part, vegetation patches
//! are the most textured windows of all.

use std::path::{Path, PathBuf};

use dataset_io::GrayImage;

use crate::SynthError;
use crate::rng::hash;

/// Side of a facade or vegetation patch, pixels (the tile is twice as large).
const PATCH: usize = 128;

/// A seamless gray tile: a patch of a photograph and its mirror images.
#[derive(Clone, PartialEq)]
pub struct PhotoTile {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

impl PhotoTile {
    fn mirrored(image: &GrayImage, x0: usize, y0: usize, w: usize, h: usize) -> Self {
        let (width, height) = (2 * w, 2 * h);
        let mut pixels = Vec::with_capacity(width * height);
        for y in 0..height {
            let sy = if y < h { y } else { 2 * h - 1 - y };
            for x in 0..width {
                let sx = if x < w { x } else { 2 * w - 1 - x };
                pixels.push(image.as_raw()[(y0 + sy) * image.width() as usize + x0 + sx]);
            }
        }
        Self { width, height, pixels }
    }

    /// Width and height, texels (powers of two).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The texel at `(x, y)`, wrapping, gray level.
    pub fn texel(&self, x: usize, y: usize) -> f32 {
        f32::from(self.pixels[(y % self.height) * self.width + x % self.width])
    }

    /// Mean and standard deviation of the tile's gray levels.
    pub fn statistics(&self) -> (f64, f64) {
        let n = self.pixels.len() as f64;
        let mean = self.pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let var = self.pixels.iter().map(|&p| (f64::from(p) - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }
}

/// Tiles cut from photographs, by what they cover.
#[derive(Clone, PartialEq)]
pub struct PhotoTextures {
    /// Where the photographs came from (for messages).
    source: PathBuf,
    facades: Vec<PhotoTile>,
    road: Vec<PhotoTile>,
    vegetation: Vec<PhotoTile>,
    fingerprint: u64,
}

impl PhotoTextures {
    /// Reads every PNG image of `dir` (in name order), as gray.
    pub fn load(dir: &Path) -> Result<Self, SynthError> {
        let invalid =
            |message: String| SynthError::Invalid(format!("--textures {}: {message}", dir.display()));
        let entries = std::fs::read_dir(dir).map_err(|e| invalid(e.to_string()))?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
            .collect();
        paths.sort();
        if paths.is_empty() {
            return Err(invalid("no PNG images in the folder".into()));
        }
        let mut images = Vec::with_capacity(paths.len());
        for path in &paths {
            let image = image::open(path).map_err(|e| {
                SynthError::Invalid(format!("{}: cannot read as an image: {e}", path.display()))
            })?;
            images.push(image.to_luma8());
        }
        Self::from_images(dir, &images)
    }

    /// Cuts tiles from gray images (each at least 256×256); `source` names them in messages.
    pub fn from_images(source: &Path, images: &[GrayImage]) -> Result<Self, SynthError> {
        let mut facades = Vec::new();
        let mut road = Vec::new();
        let mut candidates: Vec<(f64, PhotoTile)> = Vec::new();
        for image in images {
            let (w, h) = (image.width() as usize, image.height() as usize);
            if w < 2 * PATCH || h < 2 * PATCH {
                return Err(SynthError::Invalid(format!(
                    "{}: images must be at least {} pixels on each side, one is {w}×{h}",
                    source.display(),
                    2 * PATCH
                )));
            }
            // Road: the bottom rows, half as tall as wide.
            for k in 0..(w / (2 * PATCH)) {
                road.push(PhotoTile::mirrored(image, k * 2 * PATCH, h - PATCH, 2 * PATCH, PATCH));
            }
            // Facades: the upper part.
            for k in 0..(w / PATCH) {
                facades.push(PhotoTile::mirrored(image, k * PATCH, 0, PATCH, PATCH));
            }
            // Vegetation candidates: every window of the image, by its texture (mean absolute
            // difference of neighbours).
            for y in (0..=h - PATCH).step_by(PATCH / 2) {
                for x in (0..=w - PATCH).step_by(PATCH / 2) {
                    let tile = PhotoTile::mirrored(image, x, y, PATCH, PATCH);
                    candidates.push((texture_energy(&tile), tile));
                }
            }
        }
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        let vegetation: Vec<PhotoTile> = candidates.into_iter().take(8).map(|(_, t)| t).collect();
        let mut parts: Vec<u64> = Vec::new();
        for tile in facades.iter().chain(&road).chain(&vegetation) {
            parts.push(hash(&tile.pixels.iter().map(|&p| u64::from(p)).collect::<Vec<_>>()));
        }
        Ok(Self { source: source.to_path_buf(), facades, road, vegetation, fingerprint: hash(&parts) })
    }

    /// The folder the photographs came from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// A hash of every tile: equal for the same photographs.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// The facade tile for style `k` (the tiles in turn).
    pub fn facade(&self, k: usize) -> &PhotoTile {
        &self.facades[k % self.facades.len()]
    }

    /// The road tile for seed `seed`.
    pub fn road(&self, seed: u64) -> &PhotoTile {
        &self.road[(seed as usize) % self.road.len()]
    }

    /// The `k`-th vegetation tile (in turn).
    pub fn vegetation(&self, k: usize) -> &PhotoTile {
        &self.vegetation[k % self.vegetation.len()]
    }
}

impl std::fmt::Debug for PhotoTextures {
    /// The folder and the fingerprint: the tiles themselves are megabytes.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PhotoTextures({}, {:016x})", self.source.display(), self.fingerprint)
    }
}

/// Mean absolute difference between horizontal and vertical neighbours, gray levels.
fn texture_energy(tile: &PhotoTile) -> f64 {
    let (w, h) = tile.size();
    let mut sum = 0.0;
    for y in 0..h / 2 {
        for x in 0..w / 2 {
            let c = tile.texel(x, y);
            sum += f64::from((c - tile.texel(x + 1, y)).abs() + (c - tile.texel(x, y + 1)).abs());
        }
    }
    sum / (w * h / 4) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A street-like test image: a gradient with a checkerboard and a dark band at the bottom.
    fn image(seed: u32) -> GrayImage {
        GrayImage::from_fn(512, 300, |x, y| {
            let check = if ((x / 7) + (y / 5) + seed).is_multiple_of(2) { 40 } else { 0 };
            let band = if y > 220 { 60 } else { 0 };
            image::Luma([(30 + (x * 150 / 512) + check + band) as u8])
        })
    }

    #[test]
    fn tiles_keep_the_statistics_of_their_patches_and_tile_without_seams() {
        let source = image(0);
        let textures = PhotoTextures::from_images(Path::new("test"), &[source.clone(), image(1)]).unwrap();
        let tile = textures.road(0);
        let (w, h) = tile.size();
        assert_eq!((w, h), (4 * PATCH, 2 * PATCH));
        // The road tile mirrors the bottom rows of the first image: the same mean and spread.
        let patch: Vec<f64> = (300 - PATCH..300)
            .flat_map(|y| (0..2 * PATCH).map(move |x| (x, y)))
            .map(|(x, y)| f64::from(source.get_pixel(x as u32, y as u32).0[0]))
            .collect();
        let mean = patch.iter().sum::<f64>() / patch.len() as f64;
        let spread = (patch.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / patch.len() as f64).sqrt();
        let (tile_mean, tile_spread) = tile.statistics();
        assert!((tile_mean - mean).abs() < 1e-9 && (tile_spread - spread).abs() < 1e-9);
        // Seamless: each edge texel equals the one across the wrap.
        for y in 0..h {
            assert_eq!(tile.texel(0, y), tile.texel(w - 1, y));
        }
        for x in 0..w {
            assert_eq!(tile.texel(x, 0), tile.texel(x, h - 1));
        }
        assert_ne!(
            textures.fingerprint(),
            PhotoTextures::from_images(Path::new("test"), &[image(1)]).unwrap().fingerprint()
        );
    }

    #[test]
    fn a_folder_without_usable_images_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let message = PhotoTextures::load(dir.path()).unwrap_err().to_string();
        assert!(
            message.contains("no PNG images") && message.contains(&dir.path().display().to_string()),
            "{message}"
        );
        std::fs::write(dir.path().join("broken.png"), b"not a png").unwrap();
        let message = PhotoTextures::load(dir.path()).unwrap_err().to_string();
        assert!(message.contains("broken.png") && message.contains("cannot read"), "{message}");
        let small = GrayImage::new(100, 80);
        let message = PhotoTextures::from_images(Path::new("small"), &[small]).unwrap_err().to_string();
        assert!(message.contains("at least 256") && message.contains("100×80"), "{message}");
    }
}
