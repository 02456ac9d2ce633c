//! The whole extraction, stage by stage, as ORB-SLAM2's `ORBextractor::operator()`.

use crate::blur::{BlurScratch, blur_bordered};
use crate::descriptor::{Descriptor, compute_all, round_even};
use crate::fast::{Corner, score_map_in, window_corners};
use crate::image::{ImageError, ImageView, PaddedImage};
use crate::orientation::{CirclePatch, HALF_PATCH_SIZE, ic_angle_deg};
use crate::params::{OrbParams, ParamsError};
use crate::pyramid::{EDGE_THRESHOLD, Pyramid};
use crate::quadtree::{Candidate, Quadtree};

/// Side of the square cells FAST runs in, pixels.
pub const CELL_SIZE: f32 = 30.0;
/// Size of the descriptor patch at level 0, pixels (ORB-SLAM2's `PATCH_SIZE`).
pub const PATCH_SIZE: f32 = 31.0;

/// A keypoint as ORB-SLAM2 reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column in level-0 pixels.
    pub x: f32,
    /// Row in level-0 pixels.
    pub y: f32,
    /// Pyramid level it was found in.
    pub octave: u8,
    /// Orientation, degrees in `[0, 360)`, image axes (x right, y down).
    pub angle_deg: f32,
    /// FAST score.
    pub response: f32,
    /// Diameter of the descriptor patch in level-0 pixels (31 · scale, truncated).
    pub size: f32,
}

/// A keypoint in the coordinates of its own level (before scaling to level 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelKeypoint {
    /// Column in level pixels (integer for FAST corners).
    pub x: f32,
    /// Row in level pixels.
    pub y: f32,
    /// FAST score.
    pub response: f32,
    /// Orientation, degrees.
    pub angle_deg: f32,
}

/// Keypoints and their descriptors, in ORB-SLAM2's output order (level by level).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// One descriptor per keypoint.
    pub descriptors: Vec<Descriptor>,
}

/// Why extraction cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExtractError {
    /// The parameters are out of range.
    #[error(transparent)]
    Params(#[from] ParamsError),
    /// The image buffer is unusable.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The image is smaller than the extractor's borders need.
    #[error("the image is {width}×{height}; ORB extraction needs at least {min}×{min} pixels")]
    TooSmall {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Minimum side, pixels.
        min: usize,
    },
}

/// Smallest image side the extractor accepts: the two cell borders plus one cell.
pub const MIN_IMAGE_SIDE: usize = 2 * (EDGE_THRESHOLD - 3) + CELL_SIZE as usize;

/// Scratch of the per-level detection stages.
#[derive(Clone, Debug, Default)]
pub struct DetectScratch {
    map: Vec<u8>,
    cell: Vec<Corner>,
    candidates: Vec<Candidate>,
    kept: Vec<LevelKeypoint>,
    tree: Quadtree,
}

/// The 30-pixel cell grid FAST runs on in one level, as ORB-SLAM2's `ComputeKeyPointsOctTree`
/// lays it out. Coordinates are level pixels of the interior (no border).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellGrid {
    /// Left and top edge of the grid (`EDGE_THRESHOLD − 3`).
    pub min_border: i32,
    /// Right edge of the grid (exclusive).
    pub max_x: i32,
    /// Bottom edge of the grid (exclusive).
    pub max_y: i32,
    /// Cells per row.
    pub n_cols: i32,
    /// Cells per column.
    pub n_rows: i32,
    /// Cell width, pixels (before the 6-pixel overlap).
    pub w_cell: i32,
    /// Cell height, pixels.
    pub h_cell: i32,
}

/// The window FAST looks at for one cell: `x0..x1 × y0..y1` in level pixels (overlap included).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellWindow {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
    /// Right column (exclusive).
    pub x1: usize,
    /// Bottom row (exclusive).
    pub y1: usize,
}

impl CellGrid {
    /// The grid of a `width × height` level; `None` when the level has no full cell.
    pub fn new(width: usize, height: usize) -> Option<Self> {
        let (cols, rows) = (width as i32, height as i32);
        let min_border = (EDGE_THRESHOLD - 3) as i32;
        let (max_x, max_y) = (cols - EDGE_THRESHOLD as i32 + 3, rows - EDGE_THRESHOLD as i32 + 3);
        let (w, h) = ((max_x - min_border) as f32, (max_y - min_border) as f32);
        let n_cols = (w / CELL_SIZE) as i32;
        let n_rows = (h / CELL_SIZE) as i32;
        if n_cols <= 0 || n_rows <= 0 {
            return None;
        }
        let w_cell = (w / n_cols as f32).ceil() as i32;
        let h_cell = (h / n_rows as f32).ceil() as i32;
        Some(Self { min_border, max_x, max_y, n_cols, n_rows, w_cell, h_cell })
    }

    /// The windows of the cells that exist, row by row, in the order ORB-SLAM2 visits them.
    pub fn windows(&self) -> impl Iterator<Item = CellWindow> + '_ {
        (0..self.n_rows).flat_map(move |i| {
            let ini_y = self.min_border + i * self.h_cell;
            let end_y = (ini_y + self.h_cell + 6).min(self.max_y);
            (0..self.n_cols).filter_map(move |j| {
                let ini_x = self.min_border + j * self.w_cell;
                if ini_y >= self.max_y - 3 || ini_x >= self.max_x - 6 {
                    return None;
                }
                let end_x = (ini_x + self.w_cell + 6).min(self.max_x);
                Some(CellWindow {
                    x0: ini_x as usize,
                    y0: ini_y as usize,
                    x1: end_x as usize,
                    y1: end_y as usize,
                })
            })
        })
    }

    /// A FAST corner found at `(x, y)` (level pixels) as a quadtree candidate: relative to the
    /// grid's corner, as ORB-SLAM2 keeps them.
    pub fn candidate(&self, x: usize, y: usize, score: u8) -> Candidate {
        Candidate {
            x: (x as i32 - self.min_border) as f32,
            y: (y as i32 - self.min_border) as f32,
            response: f32::from(score),
        }
    }

    /// The quadtree keeps `wanted` well-spread `candidates`, returned in level coordinates without
    /// orientation; `tree.kept()` then holds the index of each one's candidate.
    pub fn distribute(
        &self,
        candidates: &[Candidate],
        wanted: usize,
        tree: &mut Quadtree,
        out: &mut Vec<LevelKeypoint>,
    ) {
        out.clear();
        let kept =
            tree.distribute(candidates, self.max_x - self.min_border, self.max_y - self.min_border, wanted);
        out.extend(kept.iter().map(|&k| {
            let c = candidates[k];
            LevelKeypoint {
                x: c.x + self.min_border as f32,
                y: c.y + self.min_border as f32,
                response: c.response,
                angle_deg: 0.0,
            }
        }));
    }
}

/// FAST scores of a level's cells (stage 1 of detection), made at the lower threshold `min_th`:
/// a pixel's score does not depend on the threshold (a corner at `t` is a pixel whose score is
/// at least `t`), so this one map serves both of ORB-SLAM2's thresholds.
pub fn fast_scores(level: &PaddedImage, min_th: u8, map: &mut Vec<u8>) {
    // Only the centres some cell looks at: inside the grid, 3 pixels from its edges.
    let area = CellGrid::new(level.width(), level.height()).map_or((0, 0, 0, 0), |g| {
        let inset = |v: i32| (v.max(0) as usize).saturating_sub(3);
        ((g.min_border + 3) as usize, (g.min_border + 3) as usize, inset(g.max_x), inset(g.max_y))
    });
    score_map_in(level.interior(), min_th, area, map);
}

/// The corners of every 30-pixel cell (6 pixels of overlap) read from the level's score `map`
/// (made by [`fast_scores`] at `min_th` or lower): those at `ini_th`, or in cells where there are
/// none, those at `min_th` (stage 2) — what ORB-SLAM2 gets by running FAST on each cell, again at
/// `min_th` where the first run found nothing. Positions are relative to the cell grid's corner,
/// as ORB-SLAM2 keeps them.
pub fn cell_candidates(
    level: &PaddedImage,
    map: &[u8],
    ini_th: u8,
    min_th: u8,
    scratch: &mut DetectScratch,
    out: &mut Vec<Candidate>,
) {
    out.clear();
    let Some(grid) = CellGrid::new(level.width(), level.height()) else { return };
    let width = level.width();
    for CellWindow { x0, y0, x1, y1 } in grid.windows() {
        scratch.cell.clear();
        window_corners(map, width, (x0, y0, x1, y1), ini_th, &mut scratch.cell);
        if scratch.cell.is_empty() {
            window_corners(map, width, (x0, y0, x1, y1), min_th, &mut scratch.cell);
        }
        for c in &scratch.cell {
            out.push(grid.candidate(x0 + usize::from(c.x), y0 + usize::from(c.y), c.score));
        }
    }
}

/// The quadtree keeps `wanted` well-spread candidates (stage 3), in level coordinates, without
/// orientation.
pub fn distribute_candidates(
    level: &PaddedImage,
    candidates: &[Candidate],
    wanted: usize,
    tree: &mut Quadtree,
    out: &mut Vec<LevelKeypoint>,
) {
    out.clear();
    if let Some(grid) = CellGrid::new(level.width(), level.height()) {
        grid.distribute(candidates, wanted, tree, out);
    }
}

/// FAST on cells with the threshold fallback and the quadtree: [`fast_scores`],
/// [`cell_candidates`] and [`distribute_candidates`] in a row. Appends to `out`.
pub fn detect_level(
    level: &PaddedImage,
    ini_th: u8,
    min_th: u8,
    wanted: usize,
    scratch: &mut DetectScratch,
    out: &mut Vec<LevelKeypoint>,
) {
    let mut map = std::mem::take(&mut scratch.map);
    let mut candidates = std::mem::take(&mut scratch.candidates);
    let mut kept = std::mem::take(&mut scratch.kept);
    fast_scores(level, min_th, &mut map);
    cell_candidates(level, &map, ini_th, min_th, scratch, &mut candidates);
    distribute_candidates(level, &candidates, wanted, &mut scratch.tree, &mut kept);
    out.extend_from_slice(&kept);
    (scratch.map, scratch.candidates, scratch.kept) = (map, candidates, kept);
}

/// Level keypoints in level-0 pixels, with their octave and patch size (the last stage).
pub fn scale_keypoints(keys: &[LevelKeypoint], octave: usize, scale: f32, out: &mut Vec<Keypoint>) {
    let size = (PATCH_SIZE * scale) as i32 as f32;
    out.extend(keys.iter().map(|k| Keypoint {
        x: if octave == 0 { k.x } else { k.x * scale },
        y: if octave == 0 { k.y } else { k.y * scale },
        octave: octave as u8,
        angle_deg: k.angle_deg,
        response: k.response,
        size,
    }));
}

crate::simd::multiversion! {
/// Sets the intensity-centroid angle of each keypoint, measured on the unblurred padded level.
pub fn compute_orientations(level: &PaddedImage, keypoints: &mut [LevelKeypoint]) {
    let circle = CirclePatch::new();
    let stride = level.stride();
    debug_assert!(level.border() + 1 >= HALF_PATCH_SIZE.saturating_sub(3));
    for kp in keypoints {
        let (x, y) = (round_even(kp.x) as usize, round_even(kp.y) as usize);
        let centre = level.origin() + y * stride + x;
        kp.angle_deg = ic_angle_deg(level.raw(), stride, centre, &circle);
    }
}
}

/// Blurs a level into `out` (tightly packed, the level's size), as ORB-SLAM2 blurs a clone of the
/// level before descriptors; the level's reflected border serves as the filter's.
pub fn blur_level(level: &PaddedImage, out: &mut Vec<u8>, scratch: &mut BlurScratch) {
    out.resize(level.width() * level.height(), 0);
    blur_bordered(level, out, scratch);
}

/// Descriptors of level keypoints from their blurred level (`width` pixels a row), appended to
/// `out`.
pub fn compute_descriptors(
    blurred: &[u8],
    width: usize,
    keypoints: &[LevelKeypoint],
    out: &mut Vec<Descriptor>,
) {
    let at = |kp: &LevelKeypoint| (round_even(kp.x) as usize, round_even(kp.y) as usize, kp.angle_deg);
    compute_all(blurred, width, keypoints.iter().map(at), out);
}

/// The ORB extractor with all its buffers, reused from one image to the next.
#[derive(Clone, Debug)]
pub struct OrbExtractor {
    params: OrbParams,
    scales: Vec<f32>,
    per_level: Vec<usize>,
    pyramid: Pyramid,
    detect: DetectScratch,
    level_keys: Vec<LevelKeypoint>,
    blurred: Vec<u8>,
    blur: BlurScratch,
}

impl OrbExtractor {
    /// An extractor for `params`.
    pub fn new(params: OrbParams) -> Result<Self, ExtractError> {
        params.validate()?;
        Ok(Self {
            scales: params.scales(),
            per_level: params.features_per_level(),
            params,
            pyramid: Pyramid::default(),
            detect: DetectScratch::default(),
            level_keys: Vec::new(),
            blurred: Vec::new(),
            blur: BlurScratch::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &OrbParams {
        &self.params
    }

    /// Scale of each level relative to level 0.
    pub fn scales(&self) -> &[f32] {
        &self.scales
    }

    /// The pyramid of the last image.
    pub fn pyramid(&self) -> &Pyramid {
        &self.pyramid
    }

    /// Extracts keypoints and descriptors from `image` into `out` (cleared first).
    pub fn extract(&mut self, image: ImageView<'_>, out: &mut Features) -> Result<(), ExtractError> {
        let (w, h) = (image.width(), image.height());
        if w < MIN_IMAGE_SIDE || h < MIN_IMAGE_SIDE {
            return Err(ExtractError::TooSmall { width: w, height: h, min: MIN_IMAGE_SIDE });
        }
        out.keypoints.clear();
        out.descriptors.clear();
        self.pyramid.build(image, &self.scales);
        for (level_index, level) in self.pyramid.levels().iter().enumerate() {
            self.level_keys.clear();
            detect_level(
                level,
                self.params.ini_th_fast,
                self.params.min_th_fast,
                self.per_level[level_index],
                &mut self.detect,
                &mut self.level_keys,
            );
            compute_orientations(level, &mut self.level_keys);
            blur_level(level, &mut self.blurred, &mut self.blur);
            compute_descriptors(&self.blurred, level.width(), &self.level_keys, &mut out.descriptors);
            scale_keypoints(&self.level_keys, level_index, self.scales[level_index], &mut out.keypoints);
        }
        Ok(())
    }
}
