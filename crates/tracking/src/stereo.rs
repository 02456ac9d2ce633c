//! Stereo matching of a rectified pair as ORB-SLAM2's `Frame::ComputeStereoMatches`: for each left
//! keypoint, the best right keypoint by descriptor on its row band and in the disparity range,
//! refined by SAD over an 11×11 window at the keypoint's level, a parabola fit for the sub-pixel,
//! and a final rejection of matches whose SAD is far above the median.

use orb_features::matching::{SAD_OFFSETS, SAD_WINDOW, TH_HIGH, TH_LOW, stereo_sads};
use orb_features::{Features, ImageView, distance};

/// A left keypoint's match in the right image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoMatch {
    /// Column of the match in the right image, level-0 pixels.
    pub u_right: f32,
    /// Depth of the point along the optical axis, metres (`bf / disparity`).
    pub depth_m: f32,
}

/// One image of the pair: its features and the pyramid levels they were extracted from.
#[derive(Clone, Copy)]
pub struct StereoView<'a> {
    /// Keypoints and descriptors.
    pub features: &'a Features,
    /// The unblurred pyramid levels, finest first, without border (`Pyramid::views` on the CPU,
    /// the pyramid read back on the GPU).
    pub levels: &'a [ImageView<'a>],
}

const WINDOW: isize = SAD_WINDOW as isize;
/// Offsets searched around the descriptor match: `−SEARCH..=SEARCH`.
const SEARCH: isize = (SAD_OFFSETS / 2) as isize;

/// Matches every left keypoint to the right image. `scales` are the pyramid's level scales, `bf`
/// the baseline times fx (pixel·metres), `baseline_m` the baseline (the closest depth searched).
pub fn match_stereo(
    left: StereoView<'_>,
    right: StereoView<'_>,
    scales: &[f32],
    bf: f32,
    baseline_m: f32,
) -> Vec<Option<StereoMatch>> {
    let (lk, rk) = (&left.features.keypoints, &right.features.keypoints);
    let mut out = vec![None; lk.len()];
    let Some(level0) = left.levels.first() else { return out };
    let rows = level0.height();
    // Right keypoints by the rows their band covers (±2 · scale), in keypoint order, as one
    // array of (column, level, index) cut into rows: a row's candidates are read in sequence.
    let band = |kp: &orb_features::Keypoint| {
        let r = 2.0 * scales[kp.octave as usize];
        ((kp.y - r).floor().max(0.0) as usize, ((kp.y + r).ceil() as usize).min(rows - 1))
    };
    let mut row_start = vec![0usize; rows + 1];
    for kp in rk {
        let (lo, hi) = band(kp);
        for count in &mut row_start[lo + 1..=hi + 1] {
            *count += 1;
        }
    }
    for r in 0..rows {
        row_start[r + 1] += row_start[r];
    }
    let mut fill = row_start.clone();
    let mut candidates_by_row = vec![(0.0f32, 0i32, 0u32); row_start[rows]];
    for (i, kp) in rk.iter().enumerate() {
        let (lo, hi) = band(kp);
        for next in &mut fill[lo..=hi] {
            candidates_by_row[*next] = (kp.x, i32::from(kp.octave), i as u32);
            *next += 1;
        }
    }
    let (min_z, min_d) = (baseline_m, 0.0f32);
    let max_d = bf / min_z;
    let th_orb = (TH_HIGH + TH_LOW) / 2;
    let mut accepted: Vec<(i32, usize)> = Vec::new();
    for (il, kp) in lk.iter().enumerate() {
        let row = kp.y as usize;
        let Some(candidates) = row_start.get(row..row + 2).map(|r| &candidates_by_row[r[0]..r[1]]) else {
            continue;
        };
        let (min_u, max_u) = (kp.x - max_d, kp.x - min_d);
        if candidates.is_empty() || max_u < 0.0 {
            continue;
        }
        let level = i32::from(kp.octave);
        let descriptor = &left.features.descriptors[il];
        let (mut best, mut best_idx) = (TH_HIGH, None);
        for &(x, octave, ir) in candidates {
            if octave < level - 1 || octave > level + 1 || x < min_u || x > max_u {
                continue;
            }
            let d = distance(descriptor, &right.features.descriptors[ir as usize]);
            if d < best {
                best = d;
                best_idx = Some(ir as usize);
            }
        }
        let Some(ir) = best_idx.filter(|_| best < th_orb) else { continue };
        let octave = kp.octave as usize;
        let (Some(l_img), Some(r_img)) = (left.levels.get(octave), right.levels.get(octave)) else {
            continue;
        };
        let inv = 1.0 / scales[octave];
        let ul = (kp.x * inv).round() as isize;
        let vl = (kp.y * inv).round() as isize;
        let ur0 = (rk[ir].x * inv).round() as isize;
        let (w, h) = (l_img.width() as isize, l_img.height() as isize);
        if (r_img.width(), r_img.height()) != (l_img.width(), l_img.height()) {
            continue;
        }
        let ini_u = ur0 + SEARCH - WINDOW;
        let end_u = ur0 + SEARCH + WINDOW + 1;
        if ini_u < 0
            || end_u >= w
            || ur0 - SEARCH - WINDOW < 0
            || ul - WINDOW < 0
            || ul + WINDOW >= w
            || vl - WINDOW < 0
            || vl + WINDOW >= h
        {
            continue;
        }
        let (mut best_sad, mut best_inc) = (i32::MAX, 0isize);
        let Some(sads) = stereo_sads(l_img, r_img, (ul as usize, vl as usize), (ur0 - SEARCH) as usize)
        else {
            continue;
        };
        let sads = sads.map(f32::from);
        for inc in -SEARCH..=SEARCH {
            let d = sads[(SEARCH + inc) as usize];
            // ORB-SLAM2 keeps the best SAD in an int: the comparison is against the truncated value.
            if d < best_sad as f32 {
                best_sad = d as i32;
                best_inc = inc;
            }
        }
        if best_inc == -SEARCH || best_inc == SEARCH {
            continue;
        }
        let (d1, d2, d3) = (
            sads[(SEARCH + best_inc - 1) as usize],
            sads[(SEARCH + best_inc) as usize],
            sads[(SEARCH + best_inc + 1) as usize],
        );
        let delta = (d1 - d3) / (2.0 * (d1 + d3 - 2.0 * d2));
        if !(-1.0..=1.0).contains(&delta) {
            continue;
        }
        let mut best_ur = scales[octave] * (ur0 as f32 + best_inc as f32 + delta);
        let mut disparity = kp.x - best_ur;
        if disparity >= min_d && disparity < max_d {
            if disparity <= 0.0 {
                disparity = 0.01;
                best_ur = kp.x - 0.01;
            }
            out[il] = Some(StereoMatch { u_right: best_ur, depth_m: bf / disparity });
            accepted.push((best_sad, il));
        }
    }
    if accepted.is_empty() {
        return out;
    }
    accepted.sort_unstable();
    let median = accepted[accepted.len() / 2].0 as f32;
    let threshold = 1.5 * 1.4 * median;
    for &(sad, il) in accepted.iter().rev() {
        if (sad as f32) < threshold {
            break;
        }
        out[il] = None;
    }
    out
}
