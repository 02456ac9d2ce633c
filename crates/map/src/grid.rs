//! A keyframe's keypoints bucketed in square cells, for the window searches of local mapping
//! and loop closing (ORB-SLAM2's `GetFeaturesInArea`): a query looks at the cells its window
//! touches instead of every keypoint.

use crate::Feature;

/// Keypoints of one keyframe in [`KeyFrameGrid::CELL_PX`]-pixel cells. The grid covers the
/// keypoints' own extent, so it needs no image size; a window reaching past it is clipped.
#[derive(Clone, Debug)]
pub struct KeyFrameGrid {
    cols: usize,
    rows: usize,
    cells: Vec<Vec<u32>>,
}

impl KeyFrameGrid {
    /// Side of a cell, level-0 pixels.
    pub const CELL_PX: f32 = 32.0;

    /// Buckets `features` (level-0 pixel positions; a keypoint at a negative or non-finite
    /// position is left out, as no window can hold it).
    pub fn new(features: &[Feature]) -> Self {
        let cell = |v: f32| (v >= 0.0 && v.is_finite()).then(|| (v / Self::CELL_PX) as usize);
        let (mut cols, mut rows) = (1, 1);
        for f in features {
            if let (Some(cx), Some(cy)) = (cell(f.x), cell(f.y)) {
                (cols, rows) = (cols.max(cx + 1), rows.max(cy + 1));
            }
        }
        let mut cells = vec![Vec::new(); cols * rows];
        for (i, f) in features.iter().enumerate() {
            if let (Some(cx), Some(cy)) = (cell(f.x), cell(f.y)) {
                cells[cy * cols + cx].push(i as u32);
            }
        }
        Self { cols, rows, cells }
    }

    /// Indices of the keypoints of `features` (the slice the grid was built from) within
    /// `radius` pixels of `(x, y)` in x and in y, cell by cell (row-major), by index within a
    /// cell.
    pub fn near<'a>(
        &'a self,
        features: &'a [Feature],
        x: f32,
        y: f32,
        radius: f32,
    ) -> impl Iterator<Item = usize> + 'a {
        let clamp = |v: f32, n: usize| (v / Self::CELL_PX).floor().clamp(0.0, (n - 1) as f32) as usize;
        let (x0, x1) = (clamp(x - radius, self.cols), clamp(x + radius, self.cols));
        let (y0, y1) = (clamp(y - radius, self.rows), clamp(y + radius, self.rows));
        (y0..=y1).flat_map(move |cy| (x0..=x1).map(move |cx| cy * self.cols + cx)).flat_map(move |c| {
            self.cells[c].iter().map(|&i| i as usize).filter(move |&i| {
                let f = &features[i];
                (f.x - x).abs() <= radius && (f.y - y).abs() <= radius
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feature(x: f32, y: f32) -> Feature {
        Feature { x, y, octave: 0, angle_deg: 0.0, stereo: None }
    }

    #[test]
    fn a_window_finds_what_a_scan_of_every_keypoint_finds() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let features: Vec<Feature> = (0..2000).map(|_| feature(1241.0 * next(), 376.0 * next())).collect();
        let grid = KeyFrameGrid::new(&features);
        for _ in 0..300 {
            let (x, y, r) = (1400.0 * next() - 80.0, 450.0 * next() - 40.0, 60.0 * next());
            let mut found: Vec<usize> = grid.near(&features, x, y, r).collect();
            found.sort_unstable();
            let scanned: Vec<usize> = (0..features.len())
                .filter(|&i| (features[i].x - x).abs() <= r && (features[i].y - y).abs() <= r)
                .collect();
            assert_eq!(found, scanned, "window at ({x}, {y}), radius {r}");
        }
    }

    #[test]
    fn keypoints_at_bad_positions_are_left_out() {
        let features = [feature(-1.0, 5.0), feature(f32::NAN, 5.0), feature(10.0, 5.0)];
        let grid = KeyFrameGrid::new(&features);
        assert_eq!(grid.near(&features, 0.0, 5.0, 20.0).collect::<Vec<_>>(), vec![2]);
        assert_eq!(KeyFrameGrid::new(&[]).near(&[], 0.0, 0.0, 5.0).count(), 0);
    }
}
