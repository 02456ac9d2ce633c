//! Where each pyramid level of each image lives in the word buffers and its cells in the cell
//! table, and the tables the kernels read that follow from the level sizes alone (levels, resize
//! taps, cells).

use std::ops::Range;

use orb_features::CellGrid;
use orb_features::pyramid::{Tap, taps};

use super::buffers::{UNIFORM_SLOT, words_to_bytes};
use super::pipelines::folded;

/// Where one pyramid level of one image lives in the image buffers.
#[derive(Clone, Copy, Debug)]
pub(super) struct LevelLayout {
    /// First u32 word.
    pub(super) offset: u32,
    pub(super) width: usize,
    pub(super) height: usize,
}

impl LevelLayout {
    pub(super) fn words(&self) -> u32 {
        (self.width * self.height).div_ceil(4) as u32
    }
}

/// The levels of every image of a call, one after the other in the word buffers, and their cells.
pub(super) struct Layout {
    /// Per image, per level (index `image · levels + level`).
    pub(super) levels: Vec<LevelLayout>,
    /// Per level (the same for every image).
    pub(super) grids: Vec<Option<CellGrid>>,
    /// Cells of each (image, level) in the cell table.
    pub(super) cell_ranges: Vec<Range<usize>>,
    pub(super) cell_count: usize,
    pub(super) total_words: u32,
}

impl Layout {
    /// The layout of `images` images whose levels have the sizes `sizes`, finest first.
    pub(super) fn new(sizes: &[(usize, usize)], images: usize) -> Self {
        let n_levels = sizes.len();
        let mut levels = Vec::with_capacity(images * n_levels);
        let mut offset = 0u32;
        for _ in 0..images {
            for &(w, h) in sizes {
                let level = LevelLayout { offset, width: w, height: h };
                offset += level.words();
                levels.push(level);
            }
        }
        // Cells in ORB-SLAM2's order, every image's levels in turn.
        let grids: Vec<Option<CellGrid>> = sizes.iter().map(|&(w, h)| CellGrid::new(w, h)).collect();
        let mut cell_ranges = Vec::with_capacity(images * n_levels);
        let mut cell_count = 0;
        for _ in 0..images {
            for grid in &grids {
                let start = cell_count;
                cell_count += grid.iter().flat_map(CellGrid::windows).count();
                cell_ranges.push(start..cell_count);
            }
        }
        Self { levels, grids, cell_ranges, cell_count, total_words: offset }
    }

    /// The level table: `offset, width, height, 0` of every (image, level).
    pub(super) fn level_words(&self) -> Vec<u32> {
        self.levels.iter().flat_map(|l| [l.offset, l.width as u32, l.height as u32, 0]).collect()
    }

    /// The cell table: per cell, its (image, level) index and window, padded to eight words;
    /// one empty entry when there is no cell.
    pub(super) fn cell_words(&self) -> Vec<u32> {
        let n_levels = self.grids.len();
        let mut words = Vec::with_capacity(8 * self.cell_count.max(1));
        for (index, _) in self.cell_ranges.iter().enumerate() {
            for window in self.grids[index % n_levels].iter().flat_map(CellGrid::windows) {
                words.extend([
                    index as u32,
                    window.x0 as u32,
                    window.y0 as u32,
                    window.x1 as u32,
                    window.y1 as u32,
                    0,
                    0,
                    0,
                ]);
            }
        }
        if self.cell_count == 0 {
            words.extend([0u32; 8]);
        }
        words
    }

    /// Workgroups of 64 covering every word of every level, folded into 2-D past 65535.
    pub(super) fn all_words_grid(&self) -> (u32, u32) {
        folded(self.total_words.div_ceil(64).max(1))
    }
}

/// The resize taps of every level from the one before it (`index, w0 | w1 << 16` each, the x
/// taps then the y taps), and the resize parameters with one uniform slot per level (level 0's
/// unused).
pub(super) fn resize_tables(sizes: &[(usize, usize)]) -> (Vec<u32>, Vec<u8>) {
    let n_levels = sizes.len();
    let mut tap_words = Vec::new();
    let mut params = vec![0u8; (UNIFORM_SLOT as usize) * n_levels.max(1)];
    let mut scratch: Vec<Tap> = Vec::new();
    for level in 1..n_levels {
        let ((sw, sh), (dw, dh)) = (sizes[level - 1], sizes[level]);
        let x_taps = (tap_words.len() / 2) as u32;
        taps(sw, dw, true, &mut scratch);
        tap_words.extend(scratch.iter().flat_map(|t| [t.index as u32, t.w0 as u32 | (t.w1 as u32) << 16]));
        let y_taps = (tap_words.len() / 2) as u32;
        taps(sh, dh, false, &mut scratch);
        tap_words.extend(scratch.iter().flat_map(|t| [t.index as u32, t.w0 as u32 | (t.w1 as u32) << 16]));
        let words = [level as u32, level as u32 - 1, x_taps, y_taps, n_levels as u32];
        let at = level * UNIFORM_SLOT as usize;
        params[at..at + 20].copy_from_slice(&words_to_bytes(&words));
    }
    (tap_words, params)
}
