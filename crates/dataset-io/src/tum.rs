//! TUM RGB-D: `rgb.txt`, `depth.txt` (`timestamp filename` lines) and `groundtruth.txt` (TUM poses).

use std::path::{Path, PathBuf};

use geometry::Trajectory;

use crate::sequence::{Calibration, FrameRecord};
use crate::text::{data_lines, parse_f64, read_to_string};
use crate::trajectory_io::{TrajectoryFormat, read_trajectory};
use crate::{Error, Result};

/// Largest time difference between an RGB and a depth image of one frame, seconds (the default of
/// the TUM benchmark's `associate.py`).
pub const MAX_RGB_DEPTH_DIFFERENCE_S: f64 = 0.02;

fn read_list(root: &Path, name: &str) -> Result<Vec<(f64, PathBuf)>> {
    let path = root.join(name);
    let content = read_to_string(&path)?;
    let mut rows = Vec::new();
    for line in data_lines(&content) {
        let mut tokens = line.text.split_whitespace();
        let (Some(stamp), Some(file), None) = (tokens.next(), tokens.next(), tokens.next()) else {
            return Err(Error::parse(&path, line.number, "expected `timestamp filename`"));
        };
        rows.push((parse_f64(stamp, &path, line.number, 1)?, root.join(file)));
    }
    if rows.is_empty() {
        return Err(Error::invalid(&path, "no images listed"));
    }
    Ok(rows)
}

/// One-to-one association of two timestamp lists as `associate.py` does it: candidate pairs closer
/// than `max_difference_s`, taken greedily from the closest. `b` must be sorted ascending. Returns
/// `(index_a, index_b)` sorted by `index_a`.
pub fn associate_one_to_one(a: &[f64], b: &[f64], max_difference_s: f64) -> Vec<(usize, usize)> {
    let mut candidates = Vec::new();
    for (i, &ta) in a.iter().enumerate() {
        // Only b's within the window can match: find them by binary search when b is sorted.
        let start = b.partition_point(|&tb| tb < ta - max_difference_s);
        for (j, &tb) in b.iter().enumerate().skip(start) {
            let d = (ta - tb).abs();
            if tb > ta + max_difference_s {
                break;
            }
            if d < max_difference_s {
                candidates.push((d, i, j));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let (mut used_a, mut used_b) = (vec![false; a.len()], vec![false; b.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_unstable();
    pairs
}

pub(crate) fn open(root: &Path) -> Result<(Vec<FrameRecord>, Calibration, Option<Trajectory>)> {
    let rgb = read_list(root, "rgb.txt")?;
    let depth = if root.join("depth.txt").is_file() { Some(read_list(root, "depth.txt")?) } else { None };
    let records: Vec<(f64, PathBuf, Option<PathBuf>)> = match &depth {
        None => rgb.into_iter().map(|(t, p)| (t, p, None)).collect(),
        Some(depth) => {
            let sorted = |v: &[(f64, PathBuf)]| v.windows(2).all(|w| w[0].0 <= w[1].0);
            if !sorted(&rgb) || !sorted(depth) {
                return Err(Error::invalid(root, "rgb.txt and depth.txt must be sorted by time"));
            }
            let a: Vec<f64> = rgb.iter().map(|r| r.0).collect();
            let b: Vec<f64> = depth.iter().map(|d| d.0).collect();
            associate_one_to_one(&a, &b, MAX_RGB_DEPTH_DIFFERENCE_S)
                .into_iter()
                .map(|(i, j)| (rgb[i].0, rgb[i].1.clone(), Some(depth[j].1.clone())))
                .collect()
        }
    };
    if records.is_empty() {
        return Err(Error::invalid(root, "no RGB image has a depth image within 0.02 s"));
    }
    let frames = records
        .into_iter()
        .enumerate()
        .map(|(index, (timestamp_s, left, depth))| FrameRecord {
            index,
            timestamp_s,
            left,
            right: None,
            depth,
        })
        .collect();
    let gt_path = root.join("groundtruth.txt");
    let ground_truth =
        if gt_path.is_file() { Some(read_trajectory(&gt_path, TrajectoryFormat::Tum)?) } else { None };
    Ok((frames, Calibration::None, ground_truth))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn association_is_one_to_one_and_greedy() {
        let a = [0.0, 0.033, 0.066, 0.5];
        let b = [0.001, 0.030, 0.035, 0.9];
        // a[1] is 3 ms from b[1] but 2 ms from b[2]: the closer pair wins and b[1] stays free.
        assert_eq!(associate_one_to_one(&a, &b, 0.02), vec![(0, 0), (1, 2)]);
    }
}
